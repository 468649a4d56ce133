"""The converged peers solve the same NLP as ours: whole closed loops (200 steps per scenario).

fatrop and IPOPT (both to tol 1e-8) give the same thrust at every step, within 1e-4 of
the actuator range, and the same closed-loop cost as our SQP iterated to convergence with
exact cones on Clarabel (``sqp_iterations = 100``, ``norm_mode = "soc"``), within 0.5 %.
Slow (about a minute): ``python -m pytest -m slow tests/test_peer_agreement.py``.
"""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("casadi") is None, reason="needs casadi (bench extra)"),
]


@pytest.fixture(scope="module", params=["paper-w1", "paper-w2"])
def runs(request):
    from sqp_tube import scenarios
    from sqp_tube.config import TubeMPCConfig
    from sqp_tube.controller import TubeMPC
    from sqp_tube.peers.controller import CasadiTubeMPC
    from sqp_tube.simulation import simulate

    sc = scenarios.get(request.param)
    out = {p: simulate(CasadiTubeMPC(sc.path, config=sc.controller_config(), peer=p), sc) for p in ("ipopt", "fatrop")}
    cfg = sc.controller_config(TubeMPCConfig(sqp_iterations=100, norm_mode="soc"))
    out["ours"] = simulate(TubeMPC(sc.path, config=cfg, backend="clarabel"), sc)
    return out


def test_fatrop_and_ipopt_thrust_agree_at_every_step(runs):
    ipopt, fatrop = runs["ipopt"], runs["fatrop"]
    assert ipopt.fallbacks == 0 and fatrop.fallbacks == 0
    share = np.abs(fatrop.thrust - ipopt.thrust) / (ipopt.tau_max - ipopt.tau_min)
    assert share.shape == (200, 3)
    assert share.max() <= 1e-4


def test_converged_peers_cost_equals_our_converged_sqp(runs):
    ours = runs["ours"].metrics()["closed_loop_cost"]
    assert runs["ours"].fallbacks == 0
    for peer in ("ipopt", "fatrop"):
        cost = runs[peer].metrics()["closed_loop_cost"]
        assert abs(cost - ours) <= 0.005 * ours, (peer, cost, ours)
