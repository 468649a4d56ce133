"""Solver settings of the converged peers: IPOPT and fatrop, both to ``tol = 1e-8``."""

from __future__ import annotations

from typing import Any

from sqp_tube.peers.ocp import StagewiseOCP

__all__ = ["IPOPT_OPTIONS", "FATROP_OPTIONS", "TOLERANCE", "ipopt_options", "fatrop_options"]

#: Convergence tolerance of both converged peers.
TOLERANCE = 1e-8

#: IPOPT: deterministic, quiet, capped; warm start from the primal and dual guess.
IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.max_iter": 200,
    "ipopt.tol": TOLERANCE,
    "ipopt.linear_solver": "mumps",
    "ipopt.warm_start_init_point": "yes",
    "ipopt.warm_start_bound_push": 1e-6,
    "ipopt.warm_start_mult_bound_push": 1e-6,
    "ipopt.mu_init": 1e-4,
    "print_time": False,
    "record_time": True,
}

#: fatrop (structure-exploiting interior point): same tolerance, cap and initial barrier.
FATROP_OPTIONS: dict[str, Any] = {
    "tol": TOLERANCE,
    "max_iter": 200,
    "print_level": 0,
    "mu_init": 1e-4,
}


def ipopt_options(ocp: StagewiseOCP) -> dict[str, Any]:
    """``nlpsol`` options of the IPOPT peer (the OCP's structure is not used)."""
    return dict(IPOPT_OPTIONS)


def fatrop_options(ocp: StagewiseOCP) -> dict[str, Any]:
    """``nlpsol`` options of the fatrop peer: structure detected from the stage-wise
    ordering, with the equality flags of every constraint row."""
    return {
        "structure_detection": "auto",
        "equality": list(ocp.equality),
        "fatrop": dict(FATROP_OPTIONS),
        "print_time": False,
        "record_time": True,
    }
