"""Acceptance 4: iteration cap and time limit give MAX_ITER / TIME_LIMIT and the last iterate."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.qp import backend_params

import solvers
from solvers.base import QPStatus
from solvers.problems import mpc_qp

#: Back-ends that report an iteration cap as MAX_ITER (cap used in the test).
MAX_ITER_CAPS = {
    "osqp": 10,
    "clarabel": 2,
    "qpsolvers:proxqp": 1,
    "qpsolvers:piqp": 2,
    "qpsolvers:osqp": 10,
    "qpsolvers:clarabel": 2,
}
#: Back-ends that honour a time limit and report it as TIME_LIMIT.
TIME_LIMITED = ("osqp", "clarabel", "qpsolvers:osqp", "qpsolvers:clarabel")
#: Why the others are skipped.
NO_MAX_ITER = {
    "qpsolvers:daqp": "qpsolvers does not pass DAQP's exit flag: a capped solve is "
                      "classified NUMERICAL_ERROR (documented)",
    "qpsolvers:quadprog": "quadprog has no iteration cap",
    "qpsolvers:highs": "no iteration cap mapped for HiGHS",
}
NO_TIME_LIMIT = {
    "qpsolvers:proxqp": "ProxQP has no time limit",
    "qpsolvers:piqp": "PIQP has no time limit",
    "qpsolvers:daqp": "DAQP's time-limit exit flag is not passed through by qpsolvers",
    "qpsolvers:quadprog": "quadprog has no time limit",
    "qpsolvers:highs": "HiGHS status not passed through by qpsolvers",
}


@pytest.mark.parametrize("name", backend_params())
def test_iteration_cap(name: str):
    if name not in MAX_ITER_CAPS:
        pytest.skip(NO_MAX_ITER.get(name, "no iteration cap"))
    case = mpc_qp(0)
    cap = MAX_ITER_CAPS[name]
    backend = solvers.get(name, eps_abs=1e-9, eps_rel=1e-9, max_iter=cap)
    backend.setup(*case.data())
    res = backend.solve()
    assert res.status is QPStatus.MAX_ITER
    assert not res.status.usable
    assert np.all(np.isfinite(res.z)), "the last iterate must be returned"
    if name in ("osqp", "clarabel", "qpsolvers:piqp", "qpsolvers:osqp"):
        assert res.iterations == cap
    # the same back-end without the cap solves it: the cap was the reason
    free = solvers.get(name, eps_abs=1e-6, eps_rel=1e-6, max_iter=200_000)
    free.setup(*case.data())
    assert free.solve().status.usable


@pytest.mark.parametrize("name", backend_params())
def test_time_limit(name: str):
    if name not in TIME_LIMITED:
        pytest.skip(NO_TIME_LIMIT.get(name, "no time limit"))
    case = mpc_qp(0)
    backend = solvers.get(name, eps_abs=1e-12, eps_rel=1e-12, max_iter=10**6, time_limit=1e-6)
    backend.setup(*case.data())
    res = backend.solve()
    assert res.status is QPStatus.TIME_LIMIT
    assert np.all(np.isfinite(res.z)), "the last iterate must be returned"
    assert res.iterations < 10**6
    assert res.wall_time_s < 0.5


@pytest.mark.parametrize("name", backend_params(("osqp",)))
def test_osqp_time_limit_after_update(name: str):
    """OSQP counts the update time into the limit too; a later solve still stops early."""
    case = mpc_qp(0)
    backend = solvers.get(name, eps_abs=1e-12, eps_rel=1e-12, max_iter=10**6, time_limit=2e-3)
    backend.setup(*case.data())
    backend.solve()
    backend.update(q=case.q * 1.1)
    res = backend.solve()
    assert res.status is QPStatus.TIME_LIMIT
    assert res.iterations > 0
    assert np.all(np.isfinite(res.z))
