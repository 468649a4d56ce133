"""Linearised norm constraints: the curvature term, shared Hessian entries, and
SQP convergence to the same NLP solution as the exact second-order cones."""

from __future__ import annotations

import numpy as np
import pytest

from sqp_tube import scenarios
from sqp_tube.controller import TubeMPC
from sqp_tube.ocp.norms import NormMode, SoftNormConstraints
from sqp_tube.ocp.structure import SparsityBuilder


def _norm_family(shape: np.ndarray, K: int = 3):
    b = SparsityBuilder()
    x = b.variables("x", (K, 6))
    s = b.variables("s", (K, 1))
    cost = b.p_entries(x.ravel(), x.ravel())  # a diagonal cost on the same variables
    nc = SoftNormConstraints(b, "n", x, s, np.array([1.0]), shape, NormMode.LINEARIZED)
    P, A, G, slots = b.build()
    return b, x, cost, nc, P, slots


def test_shared_entries_point_at_the_cost_positions_and_own_duplicates_still_fail():
    b, x, cost, nc, P, slots = _norm_family(np.eye(6))
    # 3 blocks × 21 upper-triangle entries; the 6 diagonals of each coincide with the cost's
    assert P.nnz == 3 * 21
    diag = slots[nc.h_curv].index[:, np.flatnonzero(nc._iu == nc._ju)]
    np.testing.assert_array_equal(np.sort(diag.ravel()), np.sort(slots[cost].index.ravel()))
    dup = SparsityBuilder()
    v = dup.variables("v", 2)
    dup.p_entries(v, v)
    dup.p_entries(v, v)
    with pytest.raises(ValueError, match="same entry"):
        dup.build()


def test_curvature_is_lambda_times_the_hessian_of_the_norm():
    rng = np.random.default_rng(3)
    M = rng.normal(size=(6, 6))
    Qbar = M @ M.T + 6 * np.eye(6)
    b, x, cost, nc, P, slots = _norm_family(Qbar)
    x_hat = rng.normal(size=(3, 6))
    center = rng.normal(size=(3, 6))
    lam = np.array([2.0, 0.5, -1.0])  # a negative estimate is clipped to 0
    P_data = np.zeros(P.nnz)
    H = nc.add_curvature(slots, P_data, x_hat, center, lam)

    def norm(v, k):
        d = v - center[k]
        return np.sqrt(d @ Qbar @ d)

    h = 1e-4
    for k in range(3):
        fd = np.empty((6, 6))
        for i in range(6):
            for j in range(6):
                ei, ej = np.eye(6)[i] * h, np.eye(6)[j] * h
                fd[i, j] = (
                    norm(x_hat[k] + ei + ej, k) - norm(x_hat[k] + ei - ej, k)
                    - norm(x_hat[k] - ei + ej, k) + norm(x_hat[k] - ei - ej, k)
                ) / (4 * h * h)
        np.testing.assert_allclose(H[k], max(lam[k], 0.0) * fd, atol=1e-6)
        assert np.min(np.linalg.eigvalsh(H[k])) > -1e-12  # convex: the QP stays convex
    # written into the upper triangle of P at the blocks' positions
    Pm = P.copy()
    Pm.data = P_data
    upper = Pm.toarray()
    full = upper + upper.T - np.diag(np.diag(upper))
    for k in range(3):
        np.testing.assert_allclose(full[np.ix_(x[k], x[k])], H[k], atol=1e-14)
    assert nc.add_curvature(slots, P_data, x_hat, center, np.zeros(3)) is None


@pytest.fixture(scope="module")
def cold_plans():
    """Problem 1 at the first instant of ω2 (terminal set out of reach: slack active),
    iterated far beyond the cold start in both norm treatments."""
    sc = scenarios.get("paper-w2")
    out = {}
    for mode in ("soc", "linearized"):
        cfg = sc.controller_config().replace(
            norm_mode=mode, cold_start_iterations=40, sqp_tol=1e-12, qp_time_limit=None
        )
        ctrl = TubeMPC(sc.path, config=cfg, backend="clarabel")
        ctrl.step(0.0, sc.initial_state())
        p1 = ctrl.p1
        for _ in range(5):
            p1.solve_from(p1.z, p1.y, iterations=30)
            assert p1.timing.usable
        out[mode] = (p1, p1.z.copy())
    return out


def test_linearised_sqp_converges_to_the_solution_of_the_cones(cold_plans):
    (p_soc, w_soc), (p_lin, w_lin) = cold_plans["soc"], cold_plans["linearized"]
    # the same NLP: same optimal cost and both (nearly) feasible for it
    assert p_lin.constraint_violation(w_lin) < 1e-3
    assert p_soc.constraint_violation(w_soc) < 1e-3
    f_soc, f_lin = p_soc.cost(w_soc), p_lin.cost(w_lin)
    assert abs(f_lin - f_soc) < 1e-5 * abs(f_soc), (f_lin, f_soc)
    Z_soc, V_soc = p_soc.unpack(w_soc)
    Z_lin, V_lin = p_lin.unpack(w_lin)
    assert np.max(np.abs(Z_lin - Z_soc)) < 1e-2
    assert abs(np.linalg.norm(Z_lin[-1]) - np.linalg.norm(Z_soc[-1])) < 1e-3
