"""The comparison controllers of the paper's §V-B (design §12), on the shared OCP layer.

Each is an RTI-SQP on :mod:`sqp_tube.ocp` with hand-derived Jacobians, has a
config dataclass with design §12's defaults, and the interface of
:class:`sqp_tube.TubeMPC` (``step(t, x) -> τ``, ``reset()``, ``last``,
``history``, ``config``, ``params``, ``path``, ``name``, ``backend_name``):

============================  ======  ====================================================
class                         name    controller
============================  ======  ====================================================
:class:`ErrorModelMPC`        mpc1    Problem 1 re-solved from the measured error state, α = 1
:class:`AncillaryTubeNMPC`    mpc2    nominal Problem 1 + ancillary tracking NMPC (Mayne)
:class:`LyapunovMPC`          lmpc    vehicle-model MPC with a backstepping contraction constraint
:class:`LyapunovMPCESO`       mpc3    LMPC + linear extended state observer
============================  ======  ====================================================

:data:`sqp_tube.registry.CONTROLLERS` builds them, by name, from a scenario's
:class:`~sqp_tube.config.TubeMPCConfig`.
"""

from sqp_tube.baselines.config import (
    AncillaryTubeNMPCConfig,
    ErrorModelMPCConfig,
    LyapunovMPCConfig,
    LyapunovMPCESOConfig,
    SolverSettings,
)
from sqp_tube.baselines.lmpc import LyapunovMPC
from sqp_tube.baselines.mpc1 import ErrorModelMPC
from sqp_tube.baselines.mpc2 import AncillaryTubeNMPC
from sqp_tube.baselines.mpc3 import LyapunovMPCESO

__all__ = [
    "AncillaryTubeNMPC",
    "AncillaryTubeNMPCConfig",
    "ErrorModelMPC",
    "ErrorModelMPCConfig",
    "LyapunovMPC",
    "LyapunovMPCConfig",
    "LyapunovMPCESO",
    "LyapunovMPCESOConfig",
    "SolverSettings",
]
