"""The interface: settings, validation at the boundary, result conventions, timers."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from helpers.qp import backend_params

import solvers
from solvers.base import QPSettings, QPStatus, SOCBlocks
from solvers.kkt import kkt_residuals
from solvers.problems import catalogue, csc_with_pattern, mpc_qp, random_qp


@pytest.mark.parametrize(
    ("field", "value", "exc"),
    [("eps_abs", -1.0, ValueError), ("eps_rel", np.nan, ValueError), ("max_iter", 0, ValueError),
     ("max_iter", 1.5, TypeError), ("time_limit", 0.0, ValueError),
     ("time_limit", -2.0, ValueError), ("eps_abs", "x", TypeError), ("options", [], TypeError)],
)
def test_settings_validation_names_the_field(field, value, exc):
    with pytest.raises(exc, match=field):
        QPSettings(**{field: value})


def test_settings_build():
    s = QPSettings.build(None, eps_abs=1e-3, rho=0.5)
    assert s.eps_abs == 1e-3 and s.options == {"rho": 0.5}
    assert QPSettings().time_limit is None and QPSettings().max_iter == 4000


def test_soc_blocks_validation():
    G = csc_with_pattern(np.eye(3))
    with pytest.raises(ValueError, match="sizes"):
        SOCBlocks(G, np.zeros(3), (1, 2))
    with pytest.raises(ValueError, match="sum"):
        SOCBlocks(G, np.zeros(3), (2,))
    with pytest.raises(ValueError, match="g must have shape"):
        SOCBlocks(G, np.zeros(2), (3,))
    with pytest.raises(TypeError):
        SOCBlocks(np.eye(3), np.zeros(3), (3,))  # type: ignore[arg-type]
    assert SOCBlocks(G, np.zeros(3), [3]).sizes == (3,)


@pytest.mark.parametrize("name", backend_params())
def test_solve_before_setup(name: str):
    backend = solvers.get(name)
    with pytest.raises(RuntimeError, match="setup"):
        backend.solve()
    with pytest.raises(RuntimeError, match="setup"):
        backend.update(q=np.zeros(2))


@pytest.mark.parametrize("name", backend_params())
def test_cones_rejected_without_support(name: str):
    case = next(c for c in catalogue() if c.cones is not None)
    backend = solvers.get(name)
    if backend.supports_cones:
        backend.setup(*case.data())
        assert backend.solve().y_cone is not None
    else:
        with pytest.raises(ValueError, match="second-order cones"):
            backend.setup(*case.data())


def test_setup_validation():
    case = random_qp(0, n=5, m=4)
    backend = solvers.get("osqp")
    with pytest.raises(TypeError, match="P must be a scipy CSC"):
        backend.setup(case.P.toarray(), case.q, case.A, case.l, case.u)
    with pytest.raises(TypeError, match="A must be a scipy CSC"):
        backend.setup(case.P, case.q, case.A.tocsr(), case.l, case.u)
    lower = csc_with_pattern(np.tril(np.ones((5, 5))))
    with pytest.raises(ValueError, match="upper triangular"):
        backend.setup(lower, case.q, case.A, case.l, case.u)
    with pytest.raises(ValueError, match="q must have shape"):
        backend.setup(case.P, case.q[:2], case.A, case.l, case.u)
    with pytest.raises(ValueError, match="l must be <= u"):
        backend.setup(case.P, case.q, case.A, case.u + 1.0, case.u)
    unsorted = sp.csc_matrix((np.ones(2), np.array([1, 0]), np.array([0, 2, 2, 2, 2, 2])),
                             shape=(4, 5))
    with pytest.raises(ValueError, match="canonical"):
        backend.setup(case.P, case.q, unsorted, case.l, case.u)


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel")))
def test_setup_does_not_touch_caller_data(name: str):
    case = mpc_qp(0, horizon=3, n_soft=2)
    P, A = case.P.copy(), case.A.copy()
    backend = solvers.get(name)
    backend.setup(*case.data())
    backend.solve()
    backend.update(P_data=case.P.data * 2, A_data=case.A.data * 1.01)
    backend.solve()
    assert np.array_equal(case.P.data, P.data) and np.array_equal(case.A.data, A.data)
    assert case.P.nnz == P.nnz and case.A.nnz == A.nnz


@pytest.mark.parametrize("name", backend_params())
def test_result_conventions(name: str):
    """y > 0 on active upper bounds, < 0 on active lower bounds (OSQP convention)."""
    n = 3
    P = csc_with_pattern(np.eye(n) * 2.0)
    q = np.array([-10.0, 10.0, 0.0])  # pushes z0 up, z1 down
    A = csc_with_pattern(np.eye(n))
    l, u = -np.ones(n), np.ones(n)
    backend = solvers.get(name, eps_abs=1e-8, eps_rel=1e-8, max_iter=20000)
    backend.setup(P, q, A, l, u)
    res = backend.solve()
    assert res.status is QPStatus.SOLVED
    assert np.allclose(res.z, [1.0, -1.0, 0.0], atol=1e-4)
    assert res.y[0] > 1.0 and res.y[1] < -1.0 and abs(res.y[2]) < 1e-4
    assert np.allclose(res.y, [8.0, -8.0, 0.0], atol=1e-3)
    assert res.objective == pytest.approx(-18.0, abs=1e-3)


@pytest.mark.parametrize("name", backend_params(("clarabel",)))
def test_cone_dual_convention(name: str):
    """P z + q + A^T y - G^T y_cone = 0 with y_cone in the (self-dual) SOC."""
    case = next(c for c in catalogue() if c.name == "soc_ball_active")
    backend = solvers.get(name, eps_abs=1e-9, eps_rel=1e-9)
    backend.setup(*case.data())
    res = backend.solve()
    kkt = kkt_residuals(case.P, case.q, case.A, case.l, case.u, res, case.cones)
    assert kkt.max() < 1e-6
    yc = res.y_cone
    assert yc[0] > 1e-3  # the ball is active: a strictly positive cone multiplier
    assert yc[0] >= np.linalg.norm(yc[1:]) - 1e-8
    w = case.cones.G @ res.z + case.cones.g
    assert w[0] == pytest.approx(np.linalg.norm(w[1:]), abs=1e-6)


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel")))
def test_solver_time_is_per_solve(name: str):
    """Solver-reported time never exceeds the wall time around the call (no accumulation)."""
    case = mpc_qp(0, slack_l1=10.0)
    backend = solvers.get(name)
    backend.setup(*case.data())
    for step in range(5):
        res = backend.solve()
        assert 0.0 <= res.solve_time_s <= res.wall_time_s + 1e-6
        backend.update(q=case.q * (1 + 0.01 * step))


def test_clarabel_own_timer_is_not_per_solve():
    """Why ClarabelBackend measures solve_time_s itself: Clarabel's reported
    solve_time includes the setup time and an accumulating post-process timer."""
    case = mpc_qp(0, horizon=3, n_soft=2)
    backend = solvers.get("clarabel")
    backend.setup(*case.data())
    excess = []
    for step in range(200):
        res = backend.solve()
        excess.append(backend.reported_solve_time_s - res.wall_time_s)
        backend.update(q=case.q * (1 + 1e-3 * step))
    assert excess[0] > 0.0  # the setup time is in there
    assert np.median(excess[-20:]) > np.median(excess[:20])  # and it drifts upwards


def test_free_rows_and_empty_constraints():
    n = 3
    P = csc_with_pattern(np.eye(n))
    q = np.array([1.0, -2.0, 0.5])
    A = csc_with_pattern(np.ones((1, n)))
    for name in ("osqp", "clarabel"):
        backend = solvers.get(name, eps_abs=1e-9, eps_rel=1e-9)
        backend.setup(P, q, A, np.array([-np.inf]), np.array([np.inf]))
        res = backend.solve()
        assert res.status.usable
        assert np.allclose(res.z, -q, atol=1e-5) and res.y.tolist() == pytest.approx([0.0])


def _public_api():
    from solvers.clarabel_ import ClarabelBackend
    from solvers.faults import FaultInjectingBackend
    from solvers.kkt import kkt_residuals
    from solvers.osqp_ import OSQPBackend
    from solvers.qpsolvers_ import QpsolversBackend

    classes = [solvers.QPBackend, OSQPBackend, ClarabelBackend, QpsolversBackend,
               FaultInjectingBackend, QPSettings, SOCBlocks, solvers.QPResult, QPStatus]
    items = [(f"solvers.{f.__name__}", f) for f in (solvers.get, solvers.available,
                                                     kkt_residuals)]
    for cls in classes:
        items.append((cls.__name__, cls))
        for attr, member in vars(cls).items():
            if attr.startswith("_"):
                continue
            if callable(member) or isinstance(member, property):
                items.append((f"{cls.__name__}.{attr}", member))
    return items


@pytest.mark.parametrize(("label", "obj"), _public_api(), ids=lambda x: x if isinstance(x, str)
                         else "")
def test_public_api_is_documented(label, obj):
    doc = obj.__doc__ if not isinstance(obj, property) else obj.fget.__doc__
    inherited = label.split(".")[-1] in vars(solvers.QPBackend) and "." in label
    assert (doc and doc.strip()) or inherited, f"{label} has no docstring"
