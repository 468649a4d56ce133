"""Factories ``factory(path, params, config, backend) -> controller`` for ``sqp-tube``.

``config`` is the scenario's :class:`~sqp_tube.config.TubeMPCConfig` with the
command-line options applied; each factory keeps what its controller shares
with it (δ, the QP settings, and for MPC1/MPC2 the Problem 1/2 weights, sets,
α and norm mode) and takes SPEC §12's defaults for the rest. MPC1 always uses
α = 1 (the actual thrust limits); the LMPC family ignores the error-model
settings. Like :class:`~sqp_tube.TubeMPC`, the error-model controllers reject
``prediction_hold="thrust"`` (``NotImplementedError``).
"""

from __future__ import annotations

from collections.abc import Callable

from sqp_tube.config import TubeMPCConfig
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path

__all__ = ["FACTORIES", "make_mpc1", "make_mpc2", "make_lmpc", "make_mpc3"]


def _error_input_only(config: TubeMPCConfig) -> None:
    if config.prediction_hold != "error_input":
        raise NotImplementedError("prediction_hold='thrust' is not available yet")


def make_mpc1(path: Path, params: AUVParams, config: TubeMPCConfig, backend):
    """MPC1 (:class:`~sqp_tube.baselines.ErrorModelMPC`) with the scenario's settings."""
    from sqp_tube.baselines.config import ErrorModelMPCConfig
    from sqp_tube.baselines.mpc1 import ErrorModelMPC

    _error_input_only(config)
    return ErrorModelMPC(path, params, ErrorModelMPCConfig.from_tube_config(config), backend)


def make_mpc2(path: Path, params: AUVParams, config: TubeMPCConfig, backend):
    """MPC2 (:class:`~sqp_tube.baselines.AncillaryTubeNMPC`) with the scenario's settings."""
    from sqp_tube.baselines.config import AncillaryTubeNMPCConfig
    from sqp_tube.baselines.mpc2 import AncillaryTubeNMPC

    _error_input_only(config)
    return AncillaryTubeNMPC(path, params, AncillaryTubeNMPCConfig.from_tube_config(config), backend)


def make_lmpc(path: Path, params: AUVParams, config: TubeMPCConfig, backend):
    """LMPC (:class:`~sqp_tube.baselines.LyapunovMPC`): SPEC §12 weights, the scenario's δ."""
    from sqp_tube.baselines.config import LyapunovMPCConfig
    from sqp_tube.baselines.lmpc import LyapunovMPC

    return LyapunovMPC(path, params, LyapunovMPCConfig.from_tube_config(config), backend)


def make_mpc3(path: Path, params: AUVParams, config: TubeMPCConfig, backend):
    """MPC3 (:class:`~sqp_tube.baselines.LyapunovMPCESO`): SPEC §12 weights, the scenario's δ."""
    from sqp_tube.baselines.config import LyapunovMPCESOConfig
    from sqp_tube.baselines.mpc3 import LyapunovMPCESO

    return LyapunovMPCESO(path, params, LyapunovMPCESOConfig.from_tube_config(config), backend)


#: Controller name (``--controller``) → factory, in the paper's order.
FACTORIES: dict[str, Callable] = {"mpc1": make_mpc1, "mpc2": make_mpc2, "mpc3": make_mpc3, "lmpc": make_lmpc}
