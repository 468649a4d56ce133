"""The controller registry: name → factory, and the checks of controller and back-end names.

Every front end — the ``sqp-tube`` command line, the campaign, the benchmarks —
builds its controllers through :data:`CONTROLLERS`, a registry of factories
``factory(path, params, config, backend) -> controller``. ``config`` is the
scenario's :class:`~sqp_tube.config.TubeMPCConfig` with the front end's options
applied; each comparison controller keeps what it shares with it (δ, the QP
settings, and for MPC1/MPC2 the Problem 1/2 weights, sets, α and norm mode) and
takes its own defaults for the rest (design §12). MPC1 always uses α = 1 (the
actual thrust limits); the LMPC family ignores the error-model settings. Like
:class:`~sqp_tube.TubeMPC`, the error-model controllers reject
``prediction_hold="thrust"`` (``NotImplementedError``).

A new controller becomes available by :func:`register_controller`. The comparison
controllers are imported when first built.

>>> from sqp_tube.registry import CONTROLLERS
>>> list(CONTROLLERS)
['tube', 'mpc1', 'mpc2', 'mpc3', 'lmpc']
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import solvers
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import DEFAULT_BACKEND, TubeMPC
from sqp_tube.params import AUVParams
from sqp_tube.paths import Path

__all__ = [
    "BASELINE_CONTROLLERS",
    "CONTROLLERS",
    "ControllerFactory",
    "UsageError",
    "check_backend",
    "check_controllers",
    "make_lmpc",
    "make_mpc1",
    "make_mpc2",
    "make_mpc3",
    "make_tube",
    "register_controller",
]

#: ``factory(path, params, config, backend) -> controller`` with the TubeMPC interface.
ControllerFactory = Callable[[Path, AUVParams, TubeMPCConfig, Any], Any]


class UsageError(Exception):
    """A bad name or option given by a user: front ends report it and exit with code 2."""


def _error_input_only(config: TubeMPCConfig) -> None:
    if config.prediction_hold != "error_input":
        raise NotImplementedError("prediction_hold='thrust' is not available yet")


def make_tube(path: Path, params: AUVParams, config: TubeMPCConfig, backend) -> TubeMPC:
    """The tube MPC (:class:`~sqp_tube.TubeMPC`) with the scenario's settings."""
    return TubeMPC(path, params=params, config=config, backend=backend)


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
    """LMPC (:class:`~sqp_tube.baselines.LyapunovMPC`): design §12 weights, the scenario's δ."""
    from sqp_tube.baselines.config import LyapunovMPCConfig
    from sqp_tube.baselines.lmpc import LyapunovMPC

    return LyapunovMPC(path, params, LyapunovMPCConfig.from_tube_config(config), backend)


def make_mpc3(path: Path, params: AUVParams, config: TubeMPCConfig, backend):
    """MPC3 (:class:`~sqp_tube.baselines.LyapunovMPCESO`): design §12 weights, the scenario's δ."""
    from sqp_tube.baselines.config import LyapunovMPCESOConfig
    from sqp_tube.baselines.mpc3 import LyapunovMPCESO

    return LyapunovMPCESO(path, params, LyapunovMPCESOConfig.from_tube_config(config), backend)


#: The comparison controllers of the paper's §V-B (design §12), in the paper's order.
BASELINE_CONTROLLERS = ("mpc1", "mpc2", "mpc3", "lmpc")

#: Registry of controllers selectable by name (``--controller``, campaign runs, benchmarks).
CONTROLLERS: dict[str, ControllerFactory] = {
    "tube": make_tube,
    "mpc1": make_mpc1,
    "mpc2": make_mpc2,
    "mpc3": make_mpc3,
    "lmpc": make_lmpc,
}


def register_controller(name: str, factory: ControllerFactory) -> None:
    """Make ``factory`` available under ``name`` (e.g. ``--controller name``)."""
    if not isinstance(name, str) or not name or "," in name:
        raise ValueError(f"controller name must be a non-empty str without commas, got {name!r}")
    if not callable(factory):
        raise TypeError(f"factory must be callable, got {type(factory).__name__}")
    CONTROLLERS[name] = factory


def check_controllers(names: Sequence[str]) -> list[str]:
    """``names`` as a list, each a registered controller; a :class:`UsageError` listing
    the registered ones otherwise."""
    for name in names:
        if name not in CONTROLLERS:
            raise UsageError(f"unknown controller {name!r}; available controllers: {', '.join(CONTROLLERS)}")
    return list(names)


def check_backend(name: str | None) -> str:
    """``name`` (``None``: :data:`~sqp_tube.controller.DEFAULT_BACKEND`) if that QP back-end
    is installed; a :class:`UsageError` listing the available ones otherwise."""
    if name is None:
        name = DEFAULT_BACKEND
    if not solvers.installed(name):
        raise UsageError(
            f"unknown or unavailable QP back-end {name!r}; available back-ends: {', '.join(solvers.available())}"
        )
    why = solvers.failing().get(name)
    if why is not None:
        raise UsageError(
            f"QP back-end {name!r} fails the self-check on this project's QPs ({why}); "
            f"available back-ends: {', '.join(solvers.available())}"
        )
    return name
