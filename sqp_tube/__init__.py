"""sqp_tube: real-time robust trajectory tracking of AUVs with tube-based NMPC.

The public entry points are :class:`TubeMPC` and :class:`TubeMPCConfig`, the
vehicle parameters :class:`AUVParams`, the paths in :mod:`sqp_tube.paths`, the
model functions in :mod:`sqp_tube.model` and :func:`simulate`.
"""

from sqp_tube import model, paths
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import TubeMPC
from sqp_tube.health import ControllerDegraded, NoTubeRecovery, PlanOutsideSets
from sqp_tube.params import AUVParams

__all__ = [
    "AUVParams", "ControllerDegraded", "NoTubeRecovery", "PlanOutsideSets", "TubeMPC", "TubeMPCConfig", "model",
    "paths", "simulate",
]  # fmt: skip
__version__ = "0.1.0"


def __getattr__(name: str):
    if name == "simulate":  # lazy: the simulation layer pulls in the plant and disturbances
        from sqp_tube.simulation import simulate

        return simulate
    if name == "scenarios":
        import importlib

        return importlib.import_module("sqp_tube.scenarios")
    raise AttributeError(f"module 'sqp_tube' has no attribute {name!r}")
