"""Full SQP (sqp_iterations > 1) converges to a KKT point of the NLP.

The constraint Jacobian is taken by central finite differences of the
nonlinear constraint functions — independent of the hand-derived Jacobians
that build the QPs — so this checks the whole linearisation chain.
"""

from __future__ import annotations

import numpy as np
import pytest

from sqp_tube import AUVParams, model, paths
from sqp_tube.config import TubeMPCConfig
from sqp_tube.controller import TubeMPC
from sqp_tube.disturbances import Omega1
from sqp_tube.plant import Plant


def fd_jacobian(fun, w, h=1e-6):
    c0 = fun(w)
    J = np.empty((c0.size, w.size))
    for i in range(w.size):
        e = np.zeros_like(w)
        e[i] = h
        J[:, i] = (fun(w + e) - fun(w - e)) / (2 * h)
    return J


def _converged(norm_mode):
    """Six closed-loop steps of full SQP (40 iterations, tight tolerances) under ω1. With
    exact cones every QP is Clarabel's at those tolerances (``p1_lq_solve=False``,
    ``p2_lq_solve=False``: the interior points that would take the QPs with an active cone
    stop at 1e-6 and 1e-8, and the test reads the back-end's last cone multipliers)."""
    cfg = TubeMPCConfig(
        sqp_iterations=40, sqp_tol=1e-11, qp_eps_abs=1e-10, qp_eps_rel=1e-10, qp_time_limit=None,
        norm_mode=norm_mode, p1_lq_solve=norm_mode != "soc", p2_lq_solve=norm_mode != "soc",
        initialize_lookahead=0,  # (Problem 1's QP data must be its last step's, whose rows are checked)
    )
    path = paths.Sinusoid()
    ctrl = TubeMPC(path, AUVParams(), cfg, backend="clarabel")
    plant = Plant(AUVParams(), Omega1(), substeps=10)
    x = model.vehicle_state(np.array([0.8, 0.8, 0.0, 0.0, 0.0, 0.0]), path.reference(0.0))
    for k in range(6):
        tau = ctrl.step(0.1 * k, x)
        x = plant.step(x, tau, 0.1 * k, 0.1)
    return ctrl


@pytest.fixture(scope="module")
def converged_controller():
    # linearised norms: every constraint is a row of c(w), whose Jacobian is taken here
    return _converged("linearized")


@pytest.mark.parametrize("problem", ["p1", "p2"])
def test_converged_sqp_satisfies_nlp_kkt(converged_controller, problem):
    prob = getattr(converged_controller, problem)
    assert prob.timing.usable and prob.timing.sqp_iterations > 1
    w, y = prob.z, prob.y
    jac = fd_jacobian(lambda v: prob._nlp_rows(v)[0], w)
    res = prob.kkt_residuals(w, y, jac)
    assert res["stationarity"] < 1e-6, res
    assert res["primal"] < 1e-6, res
    assert res["complementarity"] < 1e-6, res


@pytest.fixture(scope="module")
def converged_soc_controller():
    """As :func:`converged_controller`, with the norm constraints as exact cones."""
    return _converged("soc")


@pytest.mark.parametrize("problem", ["p1", "p2"])
def test_converged_sqp_with_cones_satisfies_nlp_kkt(converged_soc_controller, problem):
    """The cones ``G w + g ∈ K`` are exact (not linearised): stationarity
    ``∇f + J_cᵀ y − Gᵀ y_K = 0``, cone feasibility, dual-cone membership and
    complementarity ``(G w + g)ᵀ y_K = 0`` per cone block, with ``y_K`` the last QP's."""
    prob = getattr(converged_soc_controller, problem)
    assert prob.timing.usable and prob.timing.sqp_iterations > 1
    w, y, ws = prob.z, prob.y, prob.ws
    y_cone = ws.last.y_cone
    G = ws.G_pattern.copy()
    G.data = ws.G_data.copy()
    jac = fd_jacobian(lambda v: prob._nlp_rows(v)[0], w)
    res = prob.kkt_residuals(w, y, jac)  # rows only
    stat = prob.cost_gradient(w) + jac.T @ y - G.T @ y_cone
    assert np.max(np.abs(stat)) < 1e-6, np.max(np.abs(stat))
    assert res["primal"] < 1e-6 and res["complementarity"] < 1e-6, res
    s = G @ w + ws.g
    start = 0
    for size in ws.cone_sizes:
        blk, dual = s[start : start + size], y_cone[start : start + size]
        assert blk[0] >= np.linalg.norm(blk[1:]) - 1e-6  # w ∈ K
        assert dual[0] >= np.linalg.norm(dual[1:]) - 1e-6  # y_K ∈ K (self-dual)
        assert abs(blk @ dual) < 1e-6
        start += size
