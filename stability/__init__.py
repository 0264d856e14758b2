"""stability: the ground floor of interreality.

Physical parameters, the equations of motion (paper eqs. 1, 3, 4 and their
linearisation 5, 6), the loop step of the rig, and the theory of the Arnold
tongue, symbolic (sympy) and numeric (continuous closed form, sampled-data
boundary of the actual loop, uncertainty band). Imports nothing of the other
packages of the project.
"""

from .analysis import TongueRequest, TongueResult, check_dt, compute_tongue, derivation_dict
from .equations import (
    linear_state_matrix,
    nonlinear_rhs,
    numeric_linearisation,
)
from .params import (
    PAPER,
    Coupling,
    DampingModel,
    LoopParameters,
    PaperDefaults,
    split_abar,
)
from .sampled import (
    DiscreteLoop,
    SampledTip,
    discrete_loop,
    loop_matrix,
    sampled_boundaries,
    sampled_critical_abar,
    sampled_sensitivities,
    sampled_tip,
    spectral_radius,
)
from .step import (
    CASH_KARP,
    ButcherTableau,
    LoopTrajectory,
    initial_state,
    loop_jacobian,
    loop_step,
    parameter_vector,
    real_step,
    rk5_pendulum,
    simulate_loop,
    state_size,
    virtual_step,
)
from .symbolic import ERRATA, Derivation, Erratum, derive
from .tongue import (
    Classification,
    TongueBoundary,
    TongueTip,
    boundary_frequency,
    classify,
    critical_abar,
    critical_wbar,
    gain_margin_abar,
    loop_transfer_function,
    quartic_coefficients,
    quartic_roots,
    tongue_tip,
)
from .uncertainty import BoundaryBand, Sensitivities, boundary_band, boundary_sensitivities

try:
    from importlib.metadata import version as _v

    __version__ = _v("interreality")
except Exception:  # not installed (running from a source tree)
    __version__ = "0.0.0+unknown"

__all__ = [
    "PAPER",
    "PaperDefaults",
    "DampingModel",
    "Coupling",
    "split_abar",
    "LoopParameters",
    "ButcherTableau",
    "CASH_KARP",
    "rk5_pendulum",
    "virtual_step",
    "real_step",
    "loop_step",
    "parameter_vector",
    "initial_state",
    "state_size",
    "LoopTrajectory",
    "simulate_loop",
    "loop_jacobian",
    "nonlinear_rhs",
    "linear_state_matrix",
    "numeric_linearisation",
    "Derivation",
    "Erratum",
    "ERRATA",
    "derive",
    "TongueTip",
    "TongueBoundary",
    "Classification",
    "critical_abar",
    "critical_wbar",
    "classify",
    "tongue_tip",
    "boundary_frequency",
    "quartic_coefficients",
    "quartic_roots",
    "loop_transfer_function",
    "gain_margin_abar",
    "loop_matrix",
    "spectral_radius",
    "DiscreteLoop",
    "discrete_loop",
    "SampledTip",
    "sampled_tip",
    "sampled_critical_abar",
    "sampled_boundaries",
    "sampled_sensitivities",
    "Sensitivities",
    "BoundaryBand",
    "boundary_sensitivities",
    "boundary_band",
    "TongueRequest",
    "TongueResult",
    "compute_tongue",
    "derivation_dict",
    "check_dt",
    "__version__",
]
