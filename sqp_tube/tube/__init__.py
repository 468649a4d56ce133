"""Tube design from the model (Assumptions 1–3 of the paper, eqs. 25–28; design §9).

* :mod:`~sqp_tube.tube.region` — the region the constants must hold on;
* :mod:`~sqp_tube.tube.bounds` — certified bounds of the Jacobians over it;
* :mod:`~sqp_tube.tube.constants` — ``L_x`` (both prediction holds), ``L_ω``, sampled checks;
* :mod:`~sqp_tube.tube.contraction` — the contraction-based tightening;
* :mod:`~sqp_tube.tube.reach` — the shortest N1 whose Problem 1 reaches its terminal set;
* :mod:`~sqp_tube.tube.design` — the design, horizon validation, config resolution.
"""

from sqp_tube.tube.constants import lipschitz_disturbance, lipschitz_state, sample_region, sampled_state_gain
from sqp_tube.tube.contraction import Contraction, contraction_design
from sqp_tube.tube.design import (
    TerminalCheck,
    TubeConstantsWarning,
    TubeDesign,
    check_tightening,
    design,
    lipschitz_tightening,
    longest_horizon,
    resolve_config,
)
from sqp_tube.tube.reach import NominalReach, check_reach, nominal_reach
from sqp_tube.tube.region import Region, reference_ranges

__all__ = [
    "Contraction",
    "NominalReach",
    "Region",
    "TerminalCheck",
    "TubeConstantsWarning",
    "TubeDesign",
    "check_reach",
    "check_tightening",
    "contraction_design",
    "design",
    "lipschitz_disturbance",
    "lipschitz_state",
    "lipschitz_tightening",
    "longest_horizon",
    "nominal_reach",
    "reference_ranges",
    "resolve_config",
    "sample_region",
    "sampled_state_gain",
]
