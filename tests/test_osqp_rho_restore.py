"""``OSQPBackend.rho_restore``: ρ set back to its setting before the next matrix update."""

from __future__ import annotations

import numpy as np
import pytest

import solvers
from solvers import QPStatus
from solvers.problems import mpc_qp


@pytest.mark.parametrize("restore", [True, False])
def test_osqp_rho_restore_sets_rho_back_before_the_next_matrix_update(restore: bool):
    """``OSQPBackend.rho_restore``: a solve whose adaptive ρ moved leaves ρ there until the
    next matrix update, which then starts from the setting again (or not, without it); the
    solver's iterate is kept (the next solve of the same QP continues from it)."""
    case = mpc_qp(0, slack_l1=10.0)
    backend = solvers.get("osqp", options={"rho": 1e-4, "adaptive_rho_interval": 5})
    backend.rho_restore = restore
    backend.setup(*case.data())
    rho0 = backend._ext.get_settings().rho
    first = backend.solve()
    assert first.status is QPStatus.SOLVED
    moved = backend._ext.get_settings().rho
    assert abs(moved - rho0) > 1e-6  # (ρ = 1e-4 is far off: adaptation moved it)
    backend.update(A_data=case.A.data)
    assert backend._ext.get_settings().rho == (rho0 if restore else moved)
    again = backend.solve()  # same data: continues from its own solution
    assert again.status is QPStatus.SOLVED and again.iterations < first.iterations / 2
    np.testing.assert_allclose(again.z, first.z, atol=2e-3)  # (OSQP's tolerance 1e-5, |z| ≤ 1)
    assert abs(again.objective - first.objective) <= 1e-5 * abs(first.objective)
