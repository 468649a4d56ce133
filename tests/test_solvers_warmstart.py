"""Acceptance 5: warm starts cut OSQP's iterations (counts asserted, never wall time)."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.qp import backend_params

import solvers
from solvers.problems import mpc_qp, random_qp


def _perturbed_q(case, size: float, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return case.q + size * rng.standard_normal(case.n)


@pytest.mark.parametrize("name", backend_params(("osqp",)))
@pytest.mark.parametrize("case", [mpc_qp(0, slack_l1=10.0), random_qp(1, n=20, m=30)],
                         ids=["mpc", "random"])
def test_update_warm_start_needs_few_iterations(name: str, case):
    q1 = _perturbed_q(case, 1e-3)
    cold = solvers.get(name)
    cold.setup(case.P, q1, case.A, case.l, case.u)
    res_cold = cold.solve()
    warm = solvers.get(name)
    warm.setup(*case.data())
    assert warm.solve().status.usable
    warm.update(q=q1)  # OSQP starts from the previous solution by itself
    res_warm = warm.solve()
    assert res_cold.status.usable and res_warm.status.usable
    assert res_warm.iterations <= 0.25 * res_cold.iterations, (res_warm.iterations,
                                                             res_cold.iterations)
    assert np.max(np.abs(res_warm.z - res_cold.z)) <= 1e-2


@pytest.mark.parametrize("name", backend_params(("osqp",)))
def test_explicit_warm_start_from_perturbed_optimum(name: str):
    case = mpc_qp(1, slack_l1=10.0)
    first = solvers.get(name)
    first.setup(*case.data())
    start = first.solve()
    q1 = _perturbed_q(case, 1e-3, seed=3)
    cold = solvers.get(name, warm_starting=False)
    cold.setup(case.P, q1, case.A, case.l, case.u)
    n_cold = cold.solve().iterations
    fresh = solvers.get(name)
    fresh.setup(case.P, q1, case.A, case.l, case.u)
    fresh.warm_start(z=start.z, y=start.y)
    res = fresh.solve()
    assert res.status.usable
    assert res.iterations <= 0.25 * n_cold, (res.iterations, n_cold)


@pytest.mark.parametrize("name", backend_params(("clarabel",)))
def test_clarabel_warm_start_is_a_documented_no_op(name: str):
    case = mpc_qp(0)
    a = solvers.get(name)
    a.setup(*case.data())
    base = a.solve()
    b = solvers.get(name)
    b.setup(*case.data())
    b.warm_start(z=base.z, y=base.y)
    res = b.solve()
    assert res.iterations == base.iterations
    assert np.allclose(res.z, base.z)
