"""What every closed-loop run names: a scenario, a controller, a QP back-end, a norm treatment.

:class:`ClosedLoopSpec` is the one description of a run that the campaign's
:class:`~sqp_tube.campaign.spec.RunSpec` (one random draw of a campaign) and the
benchmarks' ``BenchmarkSpec`` (one timed configuration) share: these four fields,
the :class:`~sqp_tube.config.TubeMPCConfig` changes they imply, and the building
of the scenario's configuration and of the controller through the registry
(:data:`sqp_tube.registry.CONTROLLERS`). A subclass adds its own fields and the
configuration changes they make (:meth:`ClosedLoopSpec.config_changes`).

>>> spec = ClosedLoopSpec(scenario="paper-w1", backend="osqp")
>>> spec.build_config(spec.base_scenario()).norm_mode
'auto'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from sqp_tube import scenarios
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import DEFAULT_BACKEND
from sqp_tube.params import AUVParams
from sqp_tube.registry import CONTROLLERS

__all__ = ["ClosedLoopSpec"]


@dataclass(frozen=True, kw_only=True)
class ClosedLoopSpec:
    """A closed-loop run's scenario, controller, QP back-end and norm treatment.

    The fields are keyword-only, so that a subclass can declare its own fields
    (with or without defaults) in the order it wants.

    Attributes
    ----------
    scenario : str
        Name of the scenario (:func:`sqp_tube.scenarios.get`): the path, δ, α and ω̄.
    controller : str
        Name of the controller in :data:`sqp_tube.registry.CONTROLLERS`.
    backend : str
        QP back-end (:func:`solvers.get` name).
    norm_mode : str
        Norm treatment of the controllers' constraints (``"auto"``, ``"linearized"``,
        ``"soc"``; design §9.3).
    """

    scenario: str = "paper-w1"
    controller: str = "tube"
    backend: str = DEFAULT_BACKEND
    norm_mode: str = "auto"

    def config_changes(self) -> dict[str, Any]:
        """The :class:`~sqp_tube.config.TubeMPCConfig` fields this run sets (the
        scenario then sets ``dt``, ``alpha`` and ``omega_bar``); a subclass adds its own."""
        return {"norm_mode": self.norm_mode}

    def base_scenario(self) -> scenarios.Scenario:
        """The scenario named by :attr:`scenario`, as registered."""
        return scenarios.get(self.scenario)

    def build_config(self, sc: scenarios.Scenario) -> TubeMPCConfig:
        """The controller configuration: :meth:`config_changes` on the scenario's settings.

        Parameters
        ----------
        sc : Scenario
            The scenario the controller runs on (its δ, α and ω̄).
        """
        return sc.controller_config(TubeMPCConfig(**self.config_changes()))

    def build_controller(self, sc: scenarios.Scenario, params: AUVParams | None = None):
        """A fresh controller :attr:`controller` on the path of ``sc``, configured by
        :meth:`build_config`, solving with :attr:`backend`.

        Parameters
        ----------
        sc : Scenario
            The scenario the controller runs on.
        params : AUVParams, optional
            The controller's model (default: the nominal :class:`~sqp_tube.params.AUVParams`).

        Raises
        ------
        ValueError
            :attr:`controller` is not registered, or the configuration is invalid.
        """
        factory = CONTROLLERS.get(self.controller)
        if factory is None:
            raise ValueError(f"unknown controller {self.controller!r}; registered: {', '.join(CONTROLLERS)}")
        return factory(sc.path, AUVParams() if params is None else params, self.build_config(sc), self.backend)
