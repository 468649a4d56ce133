"""Problem 1's NLP rows and constraint violation in one compiled call, against their
composition from the model's functions (the line search's and the cold start's measure)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from sqp_tube import TubeMPC
from sqp_tube.discretization import rk4_error_input
from sqp_tube.ocp.norms import NormMode
from sqp_tube.scenarios import get


def _composed(p1, w):
    """``(c, lo, hi)`` and the L1 violation from numpy and the model's functions."""
    ws, N = p1.ws, p1.N
    A = sp.csc_matrix((ws.A_data, ws.A_pattern.indices, ws.A_pattern.indptr), shape=ws.A_pattern.shape)
    c, lo, hi = A @ w, ws.l.copy(), ws.u.copy()
    Z, V = w[p1.Z], w[p1.V]
    c[p1.dyn.rows] = Z[1:] - rk4_error_input(Z[:N], V, p1.ref.r_half(N), p1.cfg.dt, False)[0]
    lo[p1.dyn.rows] = hi[p1.dyn.rows] = 0.0
    c[p1.thrust.rows] = p1.thrust.offsets(Z[:N], p1.ref.table, p1.params.kernel_vector) / p1.params.mass_matrix_diag + V
    lo[p1.thrust.rows] = p1.f_min / p1.params.mass_matrix_diag
    hi[p1.thrust.rows] = p1.f_max / p1.params.mass_matrix_diag
    families = (
        (p1.state_set, Z[1:], w[p1.s_state[1:]] / p1.kappa, p1.cfg.varsigma),
        (p1.terminal, Z[N:], w[p1.s_term] / p1.kappa, p1.cfg.sigma),
    )
    cones = 0.0
    for fam, x, s, beta in families:
        excess = np.linalg.norm(x, axis=1) - s - beta
        if fam.mode is NormMode.LINEARIZED:
            c[fam.cut_rows] = excess + beta
            hi[fam.cut_rows] = beta
        else:
            cones += float(np.sum(np.maximum(excess, 0.0)))
    viol = float(np.sum(np.maximum(c - hi, 0.0) + np.maximum(lo - c, 0.0))) + cones
    return c, lo, hi, viol


@pytest.mark.parametrize("mode", ["linearized", "soc"])
@pytest.mark.parametrize("name", ["paper-w1", "paper-w2"])
def test_the_compiled_rows_are_the_composed_ones(name, mode):
    sc = get(name)
    backend = "osqp" if mode == "linearized" else "clarabel"
    ctrl = TubeMPC(sc.path, config=sc.controller_config().replace(norm_mode=mode), backend=backend)
    ctrl.step(0.0, sc.initial_state())
    p1 = ctrl.p1
    rng = np.random.default_rng(1)
    for scale in (0.0, 0.1, 1.0):
        w = p1.z + scale * rng.standard_normal(p1.n)
        c, lo, hi = p1._nlp_rows(w)
        c_ref, lo_ref, hi_ref, viol_ref = _composed(p1, w)
        np.testing.assert_allclose(c, c_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(lo, lo_ref, rtol=1e-15, atol=0)  # (M⁻¹ F: the rounding of ÷ against × 1/m)
        np.testing.assert_allclose(hi, hi_ref, rtol=1e-15, atol=0)
        assert p1.constraint_violation(w) == pytest.approx(viol_ref, rel=1e-12, abs=1e-12)
    w = p1.z.copy()
    w[p1.V[0, 0]] = np.nan
    assert np.isnan(p1.constraint_violation(w))
