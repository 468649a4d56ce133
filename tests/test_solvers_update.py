"""Acceptance 3: ``update`` then ``solve`` equals a fresh ``setup`` of the same data."""

from __future__ import annotations

import numpy as np
import pytest
from helpers.qp import TOLS, apply, backend_params, make, perturbed_copy, reference

import solvers
from solvers.base import QPStatus
from solvers.kkt import kkt_residuals
from solvers.problems import catalogue, random_qp

FIELD_SETS = [("q",), ("l", "u"), ("l",), ("u",), ("P_data",), ("A_data",),
              ("q", "l", "u", "P_data", "A_data")]
CONE_FIELD_SETS = [("cone_data",), ("cone_offset",), ("q", "A_data", "cone_data", "cone_offset")]


def _compare(name: str, case, fields: tuple[str, ...]) -> None:
    new = perturbed_copy(case)
    eq_rows = (np.abs(case.l) < 1e20) & (case.l == case.u)
    if "l" in fields and "u" not in fields:  # loosen, move the equality rows a little
        new["l"] = np.where(eq_rows, case.l + 0.01, case.l - 0.2)
    if "u" in fields and "l" not in fields:  # tighten where there is room
        new["u"] = np.where(eq_rows, case.u - 0.01, np.maximum(case.u - 0.1, case.l))
    chosen = {k: new[k] for k in fields}
    updated = make(name)
    updated.setup(*case.data())
    first = updated.solve()
    assert first.status.usable
    updated.update(**chosen)
    res_upd = updated.solve()
    target = apply(case, chosen)
    # equality rows take u's value when only l or only u changes: mirror that
    if "l" in fields and "u" not in fields:
        eq = (np.abs(case.l) < 1e20) & (case.l == case.u)
        target.u = np.where(eq, target.l, target.u)
    if "u" in fields and "l" not in fields:
        eq = (np.abs(case.l) < 1e20) & (case.l == case.u)
        target.l = np.where(eq, target.u, target.l)
    fresh = make(name)
    fresh.setup(*target.data())
    res_new = fresh.solve()
    assert res_new.status.usable and res_upd.status.usable
    tol = TOLS[name]
    z_scale = max(1.0, float(np.max(np.abs(res_new.z))))
    assert np.max(np.abs(res_upd.z - res_new.z)) <= 2 * tol.z * z_scale
    assert abs(res_upd.objective - res_new.objective) <= 1e-4 * max(1.0, abs(res_new.objective))
    kkt = kkt_residuals(target.P, target.q, target.A, target.l, target.u, res_upd, target.cones)
    assert kkt.max() <= 10 * tol.kkt * max(1.0, float(np.max(np.abs(target.q))))
    # the update really changed the problem (else the test proves nothing)
    if "q" in fields or "A_data" in fields or "P_data" in fields:
        assert np.max(np.abs(res_upd.z - first.z)) > 1e-6


@pytest.mark.parametrize("name", backend_params())
@pytest.mark.parametrize("fields", FIELD_SETS, ids="+".join)
def test_update_equals_fresh_setup(name: str, fields: tuple[str, ...]):
    _compare(name, random_qp(3, n=15, m=24), fields)


@pytest.mark.parametrize("name", backend_params(("clarabel",)))
@pytest.mark.parametrize("fields", CONE_FIELD_SETS, ids="+".join)
def test_cone_update_equals_fresh_setup(name: str, fields: tuple[str, ...]):
    case = next(c for c in catalogue() if c.name == "soc_two_blocks")
    _compare(name, case, fields)


@pytest.mark.parametrize("name", backend_params())
def test_structural_zero_becomes_nonzero(name: str):
    """A stored zero of A (kept at setup) can take a value later."""
    case = random_qp(0, n=10, m=15)
    zeros = np.flatnonzero(case.A.data == 0)
    assert zeros.size > 0
    A_data = case.A.data.copy()
    A_data[zeros] = 0.7
    backend = make(name)
    backend.setup(*case.data())
    backend.solve()
    backend.update(A_data=A_data)
    res = backend.solve()
    target = apply(case, {"A_data": A_data})
    ref = solvers.get("clarabel", eps_abs=1e-10, eps_rel=1e-10)
    ref.setup(*target.data())
    expect = ref.solve()
    if expect.status.usable:
        assert res.status.usable
        z_scale = max(1.0, float(np.max(np.abs(expect.z))))
        assert np.max(np.abs(res.z - expect.z)) <= 2 * TOLS[name].z * z_scale
    else:
        assert res.status is expect.status


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel", "qpsolvers:piqp")))
def test_infinite_pattern_is_frozen(name: str):
    """Entries infinite at setup stay infinite whatever update passes."""
    case = random_qp(1, n=20, m=30)
    backend = make(name)
    backend.setup(*case.data())
    ref = backend.solve()
    l, u = case.l.copy(), case.u.copy()
    l[np.abs(case.l) >= 1e20] = 123.0  # would be infeasible-looking if taken literally
    u[np.abs(case.u) >= 1e20] = -123.0
    backend.update(l=l, u=u)
    res = backend.solve()
    assert res.status is QPStatus.SOLVED
    assert np.max(np.abs(res.z - ref.z)) <= 2 * TOLS[name].z * max(1.0, np.max(np.abs(ref.z)))


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel")))
def test_debug_checks_reject_pattern_changes(name: str):
    case = random_qp(1, n=20, m=30)
    backend = make(name, debug_checks=True)
    backend.setup(*case.data())
    finite_l = int(np.flatnonzero(np.abs(case.l) < 1e20)[0])
    bad = case.l.copy()
    bad[finite_l] = -np.inf
    with pytest.raises(ValueError, match="finite at setup"):
        backend.update(l=bad)
    eq = int(np.flatnonzero((np.abs(case.l) < 1e20) & (case.l == case.u))[0])
    l2, u2 = case.l.copy(), case.u.copy()
    l2[eq] -= 1.0
    with pytest.raises(ValueError, match="equality row"):
        backend.update(l=l2, u=u2)
    two = int(np.flatnonzero((np.abs(case.l) < 1e20) & (np.abs(case.u) < 1e20)
                             & (case.l != case.u))[0])
    l3 = case.l.copy()
    l3[two] = case.u[two] + 1.0
    with pytest.raises(ValueError, match="l must be <= u"):
        backend.update(l=l3)
    # the failed updates left the numbers untouched
    res = backend.solve()
    ref = reference(case.name)
    assert np.max(np.abs(res.z - ref.z)) <= 1e-3


@pytest.mark.parametrize("name", backend_params(("osqp", "clarabel")))
def test_update_validates_shapes(name: str):
    case = random_qp(1, n=20, m=30)
    backend = make(name)
    backend.setup(*case.data())
    with pytest.raises(ValueError, match="q must have shape"):
        backend.update(q=np.zeros(3))
    with pytest.raises(ValueError, match="A_data"):
        backend.update(A_data=np.zeros(case.A.nnz + 1))
    with pytest.raises(ValueError, match="P_data"):
        backend.update(P_data=np.zeros(1))
    with pytest.raises(ValueError, match="no cones"):
        backend.update(cone_offset=np.zeros(2))
    with pytest.raises(ValueError, match="z must have shape"):
        backend.warm_start(z=np.zeros(2))


@pytest.mark.parametrize("name", ["osqp", "clarabel"])
def test_the_solver_update_calls_are_timed(name):
    """``update_wall_s`` grows with every update the solver itself takes (OSQP's and
    Clarabel's update calls) and not with a solve."""
    case = random_qp(3)
    b = make(name)
    b.setup(*case.data())
    assert b.update_wall_s == 0.0
    b.solve()
    assert b.update_wall_s == 0.0
    new = perturbed_copy(case)
    b.update(q=new["q"])
    after_q = b.update_wall_s
    assert after_q > 0.0
    b.update(A_data=new["A_data"], P_data=new["P_data"])
    after_matrices = b.update_wall_s
    assert after_matrices > after_q
    b.solve()
    assert b.update_wall_s == after_matrices


def _box_qp(backend):
    import scipy.sparse as sp

    b = solvers.get(backend)
    b.setup(sp.csc_matrix(np.eye(2)), np.zeros(2), sp.csc_matrix(np.eye(2)), -np.ones(2), np.ones(2))
    assert b.solve().status is QPStatus.SOLVED
    return b


@pytest.mark.parametrize("backend", ["osqp", "clarabel"])
def test_update_refuses_crossed_or_nan_bounds_naming_them(backend):
    """The checked update refuses l > u (and NaN) before touching the solver's data."""
    b = _box_qp(backend)
    with pytest.raises(ValueError, match=r"l and u: .*row 0 has l = 2\.0, u = 1\.0"):
        b.update(l=np.array([2.0, 0.0]), u=np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="not be NaN; row 1"):
        b.update(u=np.array([1.0, np.nan]))
    b.update(q=np.array([1.0, -1.0]))  # the refused bounds were not kept
    res = b.solve()
    assert res.status is QPStatus.SOLVED and np.allclose(res.z, [-1.0, 1.0], atol=1e-3)


def test_osqp_solve_after_a_rejected_trusted_update_fails_until_the_data_are_taken():
    """OSQP rejects data it cannot take (``update_data_vec``: l > u; ``update_data_mat``:
    a KKT matrix that is not quasi-definite), prints a line and would go on solving the
    data it had: the solve after such an update is a NUMERICAL_ERROR without a solution
    (not the old problem's SOLVED), until an update of the rejected parts is taken."""
    b = _box_qp("osqp")
    b.update_trusted(q=np.array([1.0, 1.0]), l=np.array([2.0, 0.0]), u=np.array([1.0, 1.0]))
    res = b.solve()
    assert res.status is QPStatus.NUMERICAL_ERROR and not np.isfinite(res.z).any()
    b.update_trusted(l=np.array([-1.0, -1.0]), u=np.array([1.0, 1.0]))  # the bounds, not q
    assert b.solve().status is QPStatus.NUMERICAL_ERROR
    b.update_trusted(q=np.array([1.0, 1.0]))
    res = b.solve()
    assert res.status is QPStatus.SOLVED and np.allclose(res.z, [-1.0, -1.0], atol=1e-3)
    b.update_trusted(P_data=np.array([-1e6, -1e6]))  # negative definite: OSQP cannot factorise it
    assert b.solve().status is QPStatus.NUMERICAL_ERROR
    b.update_trusted(P_data=np.array([2.0, 2.0]))
    res = b.solve()
    assert res.status is QPStatus.SOLVED and np.allclose(res.z, [-0.5, -0.5], atol=1e-3)
