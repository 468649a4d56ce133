"""``norm_mode="auto"``: exact cones where every back-end takes them, the cut elsewhere."""

from __future__ import annotations

import pytest

import solvers
from sqp_tube import TubeMPC, TubeMPCConfig, paths
from sqp_tube.baselines import ErrorModelMPC
from sqp_tube.ocp.norms import NormMode, resolve_norm_mode


@pytest.mark.parametrize(
    ("backend", "expected"),
    [
        ("clarabel", "soc"),
        ("osqp", "linearized"),
        (lambda: solvers.get("clarabel"), "soc"),
        ((solvers.get("clarabel"), solvers.get("osqp")), "linearized"),  # one without cones
    ],
)
def test_tube_mpc_resolves_auto_per_backend(backend, expected):
    ctrl = TubeMPC(paths.Sinusoid(), config=TubeMPCConfig(), backend=backend)
    assert TubeMPCConfig().norm_mode == "auto"
    assert ctrl.config.norm_mode == expected
    assert ctrl.p1.state_set.mode is NormMode(expected) and ctrl.p2.tube.mode is NormMode(expected)
    assert ctrl.backend_name.endswith("+soc") == (expected == "soc")


def test_explicit_modes_are_kept_and_cones_on_osqp_are_refused():
    assert resolve_norm_mode("linearized", ["clarabel"]) == "linearized"
    assert TubeMPC(paths.Sinusoid(), config=TubeMPCConfig(norm_mode="linearized")).config.norm_mode == "linearized"
    with pytest.raises(ValueError, match="second-order cones"):
        TubeMPC(paths.Sinusoid(), config=TubeMPCConfig(norm_mode="soc"), backend="osqp")


def test_comparison_controller_resolves_auto_too():
    mpc1 = ErrorModelMPC(paths.Sinusoid(), backend="clarabel")
    assert mpc1.problem.cfg.norm_mode == "soc" and mpc1.backend_name == "clarabel+soc"
    assert ErrorModelMPC(paths.Sinusoid(), backend="osqp").problem.cfg.norm_mode == "linearized"
