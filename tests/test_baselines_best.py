"""LMPC and MPC3 as ``sqp-tube reproduce`` builds them track as their converged SQP does.

With the tube MPC's QP tolerance (1e-5) one QP per step left them 1.6–2.3× behind
the converged controller under the 10⁵ position weights; their own tolerance (1e-8)
closes the gap without more iterations. Score: the sum of the RMS of x_e, y_e, ψ_e
after 2 s.
"""

from __future__ import annotations

import pytest

from sqp_tube import simulate
from sqp_tube.cli import CONTROLLERS
from sqp_tube.config import TubeMPCConfig
from sqp_tube.scenarios import paper_w1, paper_w2


def score(result) -> float:
    m = result.metrics()
    return m["rms_x_e_after_2s"] + m["rms_y_e_after_2s"] + m["rms_psi_e_after_2s"]


def as_reproduce_runs(name: str, sc):
    """The controller ``sqp-tube reproduce --controllers NAME`` runs (its default options)."""
    return CONTROLLERS[name](sc.path, None, sc.controller_config(TubeMPCConfig()), "clarabel")


@pytest.mark.parametrize("name", ["lmpc", "mpc3"])
@pytest.mark.parametrize("make_scenario", [paper_w1, paper_w2], ids=["w1", "w2"])
def test_reproduce_runs_lmpc_family_within_15_percent_of_converged(name, make_scenario):
    sc = make_scenario()
    ctrl = as_reproduce_runs(name, sc)
    assert ctrl.config.sqp_iterations == 1  # RTI: one QP per step
    rti = simulate(ctrl, sc)
    converged_cfg = ctrl.config.replace(sqp_iterations=100, sqp_tol=1e-10, qp_time_limit=None)
    converged = simulate(type(ctrl)(sc.path, None, converged_cfg, "clarabel"), sc)
    assert rti.fallbacks == 0 and converged.fallbacks == 0
    assert converged.columns["p1_sqp_iterations"].max() > 1  # it did iterate
    assert score(rti) == pytest.approx(score(converged), rel=0.15)


def test_the_loose_tolerance_was_the_gap():
    """At the tube MPC's 1e-5 the RTI LMPC is more than 15 % off the converged one (ω1)."""
    sc = paper_w1()
    ctrl = as_reproduce_runs("lmpc", sc)
    loose = simulate(type(ctrl)(sc.path, None, ctrl.config.replace(qp_eps_abs=1e-5, qp_eps_rel=1e-5), "clarabel"), sc)
    tight = simulate(ctrl, sc)
    assert score(loose) > 1.15 * score(tight)
