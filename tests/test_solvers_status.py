"""Acceptance 2: infeasible / unbounded statuses, and failures never escape solve.

qpsolvers solvers that do not pass their status through (daqp, quadprog) are
classified on the failure path by HiGHS LPs (solvers._diagnose); the
tests below check that this honest mapping gives the right answer too.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from helpers.qp import ALL_BACKENDS, backend_params, make

import solvers
from solvers.base import QPStatus
from solvers.problems import QPProblem, infeasible_problems, mpc_qp, unbounded_problems

INFEASIBLE = infeasible_problems()
UNBOUNDED = unbounded_problems()


def _check_not_usable(res, expected: QPStatus):
    assert res.status is expected
    assert not res.status.usable
    assert res.z.shape[0] > 0


@pytest.mark.parametrize("name", backend_params())
@pytest.mark.parametrize("case", INFEASIBLE, ids=[c.name for c in INFEASIBLE])
def test_primal_infeasible(name: str, case: QPProblem):
    backend = make(name)
    if case.cones is not None and not backend.supports_cones:
        pytest.skip(f"{name} has no cones")
    backend.setup(*case.data())
    _check_not_usable(backend.solve(), QPStatus.PRIMAL_INFEASIBLE)


@pytest.mark.parametrize("name", backend_params())
@pytest.mark.parametrize("case", UNBOUNDED, ids=[c.name for c in UNBOUNDED])
def test_dual_infeasible(name: str, case: QPProblem):
    backend = make(name)
    backend.setup(*case.data())
    _check_not_usable(backend.solve(), QPStatus.DUAL_INFEASIBLE)


@pytest.mark.parametrize("name", backend_params(("qpsolvers:quadprog",)))
def test_quadprog_semidefinite_is_numerical_error(name: str):
    """quadprog cannot take a singular P: feasible and bounded -> NUMERICAL_ERROR."""
    case = next(c for c in solvers.problems.catalogue() if c.name == "lp_vertex")
    backend = make(name)
    backend.setup(*case.data())
    assert backend.solve().status is QPStatus.NUMERICAL_ERROR


class _NaNOSQP:
    """Stands in for osqp.OSQP: reports 'solved' with a NaN primal."""

    def __init__(self, n: int, m: int) -> None:
        from osqp import SolverStatus

        info = SimpleNamespace(status_val=SolverStatus.OSQP_SOLVED, iter=7, solve_time=1e-5,
                               polish_time=0.0, obj_val=1.0, prim_res=0.0, dual_res=0.0)
        # the extension's solver object, which the back-end calls directly
        self.info = info
        self.solution = SimpleNamespace(x=np.full(n, np.nan), y=np.zeros(m))

    def solve(self):
        pass


class _NaNClarabel:
    def __init__(self, n: int, rows: int) -> None:
        import clarabel

        self.sol = SimpleNamespace(x=[np.nan] * n, z=[0.0] * rows,
                                   status=clarabel.SolverStatus.Solved, iterations=3,
                                   solve_time=1e-5, obj_val=0.0)

    def solve(self):
        return self.sol


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel")))
def test_nan_solution_labelled_solved_becomes_numerical_error(name: str):
    case = mpc_qp(0, horizon=3, n_soft=2)
    backend = make(name)
    backend.setup(*case.data())
    if name == "osqp":
        backend._ext = _NaNOSQP(case.n, case.m)
    else:
        backend._solver = _NaNClarabel(case.n, backend._form.rows)
    res = backend.solve()
    assert res.status is QPStatus.NUMERICAL_ERROR
    assert res.iterations in (3, 7)


class _Raising:
    def solve(self, *args, **kwargs):
        raise RuntimeError("solver blew up")


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel")))
def test_native_solver_exception_becomes_numerical_error(name: str):
    case = mpc_qp(0, horizon=3, n_soft=2)
    backend = make(name)
    backend.setup(*case.data())
    if name == "osqp":
        backend._ext = _Raising()  # the extension's solver object, called directly
    else:
        backend._solver = _Raising()
    res = backend.solve()
    assert res.status is QPStatus.NUMERICAL_ERROR
    assert res.z.shape == (case.n,) and res.y.shape == (case.m,)


@pytest.mark.parametrize(
    "name", backend_params(tuple(n for n in ALL_BACKENDS if n.startswith("qpsolvers:")))
)
def test_qpsolvers_exception_becomes_status(name: str, monkeypatch):
    import qpsolvers

    def boom(*args, **kwargs):
        raise ValueError("solver exploded")

    monkeypatch.setattr(qpsolvers, "solve_problem", boom)
    case = mpc_qp(0, horizon=3, n_soft=2)
    backend = make(name)
    backend.setup(*case.data())
    res = backend.solve()  # feasible and bounded: the honest mapping says NUMERICAL_ERROR
    assert res.status is QPStatus.NUMERICAL_ERROR
    infeasible = INFEASIBLE[0]
    backend.setup(*infeasible.data())
    assert backend.solve().status is QPStatus.PRIMAL_INFEASIBLE


@pytest.mark.parametrize("status", list(QPStatus))
def test_usable(status: QPStatus):
    assert status.usable == (status in (QPStatus.SOLVED, QPStatus.SOLVED_INACCURATE))
    assert QPStatus(status.value) is status


def test_osqp_status_table_covers_every_status():
    from osqp import SolverStatus

    from solvers.osqp_ import osqp_status

    mapped = {s.name: osqp_status(s.value) for s in SolverStatus}
    assert mapped["OSQP_PRIMAL_INFEASIBLE_INACCURATE"] is QPStatus.PRIMAL_INFEASIBLE
    assert mapped["OSQP_DUAL_INFEASIBLE_INACCURATE"] is QPStatus.DUAL_INFEASIBLE
    assert mapped["OSQP_TIME_LIMIT_REACHED"] is QPStatus.TIME_LIMIT
    assert mapped["OSQP_MAX_ITER_REACHED"] is QPStatus.MAX_ITER
    assert mapped["OSQP_SOLVED_INACCURATE"] is QPStatus.SOLVED_INACCURATE
    for name in ("OSQP_NON_CVX", "OSQP_SIGINT", "OSQP_UNSOLVED"):
        assert mapped[name] is QPStatus.NUMERICAL_ERROR
    assert len(mapped) == 11


def test_clarabel_status_table_covers_every_status():
    import clarabel

    from solvers.clarabel_ import _STATUS_NAMES, clarabel_status

    members = [k for k in vars(clarabel.SolverStatus) if k[0].isupper()]
    assert set(members) <= set(_STATUS_NAMES)
    assert clarabel_status(clarabel.SolverStatus.AlmostSolved) is QPStatus.SOLVED_INACCURATE
    assert clarabel_status(clarabel.SolverStatus.MaxTime) is QPStatus.TIME_LIMIT
    assert clarabel_status(clarabel.SolverStatus.AlmostDualInfeasible) is QPStatus.DUAL_INFEASIBLE
    assert clarabel_status(clarabel.SolverStatus.InsufficientProgress) is QPStatus.NUMERICAL_ERROR
