"""The controller registry (sqp_tube.registry) and the back-end capability lookup."""

from __future__ import annotations

import pytest

import solvers
from sqp_tube import cli, registry
from sqp_tube.controller import DEFAULT_BACKEND
from sqp_tube.ocp.norms import resolve_norm_mode


@pytest.mark.parametrize("name", solvers.available())
def test_capability_lookup_agrees_with_the_backend_class(name):
    assert solvers.supports_cones(name) is bool(solvers.get(name).supports_cones)
    assert solvers.installed(name)


def test_capability_lookup_of_unknown_names():
    assert solvers.supports_cones("qpsolvers:no-such-solver") is False  # the qpsolvers path passes no cones
    with pytest.raises(ValueError, match="unknown name"):
        solvers.supports_cones("nosuchsolver")
    with pytest.raises(TypeError, match="name must be a str"):
        solvers.supports_cones(3)
    assert not solvers.installed("nosuchsolver")


def test_auto_norm_mode_does_not_build_a_backend(monkeypatch):
    def no_construction(*args, **kwargs):
        raise AssertionError("resolve_norm_mode built a back-end")

    monkeypatch.setattr(solvers, "get", no_construction)
    assert resolve_norm_mode("auto", ["clarabel", "clarabel"]) == "soc"
    assert resolve_norm_mode("auto", ["clarabel", "osqp"]) == "linearized"


def test_backend_and_controller_checks():
    assert registry.check_backend(None) == DEFAULT_BACKEND == "clarabel"
    assert registry.check_backend("osqp") == "osqp"
    with pytest.raises(registry.UsageError, match="available back-ends: .*clarabel"):
        registry.check_backend("nosuchsolver")
    assert registry.check_controllers(["tube", "lmpc"]) == ["tube", "lmpc"]
    with pytest.raises(registry.UsageError, match="available controllers: tube, mpc1, mpc2, mpc3, lmpc"):
        registry.check_controllers(["mpc9"])


def test_the_cli_uses_the_one_registry():
    assert cli.CONTROLLERS is registry.CONTROLLERS
    assert cli.UsageError is registry.UsageError and cli.register_controller is registry.register_controller
