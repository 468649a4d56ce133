"""Who owns a solve's arrays: ``QPResult.fresh`` and the workspace that keeps them; who
checked them: ``QPResult.finite``.

A back-end that marks its result ``fresh`` promises arrays of the result's own (OSQP's
solution is copied out of the solver at each access); the controller's workspace then keeps
them without a copy. Any other result is copied, so that a back-end reusing its buffers
cannot change a solution the controller already took. A result marked ``finite`` was
checked by its back-end (OSQP), and the workspace does not check it again; any other is
checked there, so a non-finite solution is never usable.
"""

from __future__ import annotations

import numpy as np
import pytest

import solvers
from solvers import QPBackend, QPResult, QPStatus
from solvers.base import both_finite
from solvers.problems import mpc_qp
from sqp_tube.ocp.qp import QPWorkspace


def _workspace(backend) -> QPWorkspace:
    case = mpc_qp(0, slack_l1=10.0)
    P, q, A, l, u = case.P, case.q, case.A, case.l, case.u
    ws = QPWorkspace(P, A, backend)
    ws.P_data[:], ws.A_data[:], ws.q[:], ws.l[:], ws.u[:] = P.data, A.data, q, l, u
    ws.setup()
    return ws


def test_osqp_results_are_fresh_and_do_not_share_memory():
    backend = solvers.get("osqp")
    backend.setup(*mpc_qp(0, slack_l1=10.0).data())
    first, second = backend.solve(), backend.solve()
    assert first.fresh and second.fresh
    assert first.status is QPStatus.SOLVED and second.status is QPStatus.SOLVED
    assert first.z.dtype == np.float64 and first.y.dtype == np.float64
    assert not np.shares_memory(first.z, second.z) and not np.shares_memory(first.y, second.y)
    kept = first.z.copy()
    backend.solve()  # the solver's next solve does not write into an earlier result
    np.testing.assert_array_equal(first.z, kept)


def test_the_workspace_keeps_a_fresh_result_without_a_copy():
    ws = _workspace("osqp")
    res_z = []
    solve = ws.backend.solve

    def spy():
        res = solve()
        res_z.append(res.z)
        return res

    ws.backend.solve = spy
    info = ws.solve()
    assert info.usable and info.status == "solved"
    assert info.z is res_z[0]
    assert type(info.status) is str  # the plain text, not the enum


class _ReusingBackend(QPBackend):
    """A back-end that returns views of one buffer it overwrites at every solve (not fresh)."""

    name = "reusing"
    supports_cones = False
    supports_time_limit = False

    def __init__(self, status=QPStatus.SOLVED) -> None:
        super().__init__()
        self.status = status

    def _setup(self, P, q, A, cones) -> None:
        self._zbuf, self._ybuf = np.zeros(P.shape[0]), np.zeros(A.shape[0])
        self.count = 0

    def _update(self, q, bounds, P_data, A_data, cone_data, cone_offset) -> None:
        return None

    def _warm_start(self, z, y) -> None:
        return None

    def _solve(self) -> QPResult:
        self.count += 1
        self._zbuf[:], self._ybuf[:] = self.count, -self.count
        return QPResult(self._zbuf, self._ybuf, None, self.status, 1, 0.0, 0.0, 0.0)


def test_the_workspace_copies_a_result_that_is_not_fresh():
    ws = _workspace(_ReusingBackend())
    first = ws.solve()
    z1, y1 = first.z, first.y
    assert first.usable and z1 is not ws.backend._zbuf
    ws.solve()  # the back-end overwrites its buffer: the solution taken before stays
    assert np.all(z1 == 1.0) and np.all(y1 == -1.0)
    assert np.all(ws.last.z == 2.0)


@pytest.mark.parametrize("status", ["solved", "time_limit"])
def test_a_status_that_is_not_a_qpstatus_is_never_usable(status: str):
    ws = _workspace(_ReusingBackend(status=status))
    info = ws.solve()
    assert not info.usable
    assert info.status == status



def test_both_finite_is_all_finite_of_each():
    a, b = np.ones(5), np.full(4, 2.0)
    assert both_finite(a, b)
    big = np.full(3, 1e308)  # each finite, the sums overflow: decided entry by entry
    assert both_finite(big, big)
    for bad in (np.inf, -np.inf, np.nan):
        c = b.copy()
        c[2] = bad
        assert not both_finite(a, c) and not both_finite(c, a)
    inf_pair = np.array([np.inf]), np.array([-np.inf])  # inf + (−inf): NaN, never finite
    assert not both_finite(*inf_pair)


def test_osqp_marks_its_checked_results_finite_and_the_workspace_trusts_them():
    ws = _workspace("osqp")
    res = ws.backend.solve()
    assert res.status is QPStatus.SOLVED and res.finite
    assert np.all(np.isfinite(res.z)) and np.all(np.isfinite(res.y))
    info = ws.solve()
    assert info.usable and info.z is not None and info.y is not None


class _NaNBackend(_ReusingBackend):
    """Claims SOLVED with a NaN entry in ``z`` (or ``y``), without the ``finite`` mark."""

    def __init__(self, where: str) -> None:
        super().__init__()
        self.where = where

    def _solve(self) -> QPResult:
        res = super()._solve()
        (res.z if self.where == "z" else res.y)[0] = np.nan
        return res


@pytest.mark.parametrize("where", ["z", "y"])
def test_an_unchecked_non_finite_result_is_caught_by_the_workspace(where: str):
    ws = _workspace(_NaNBackend(where))
    info = ws.solve()
    if where == "z":
        assert not info.usable and info.z is None and info.status == "numerical_error"
    else:  # a usable primal, no duals carried on
        assert info.usable and info.y is None and np.all(np.isfinite(info.z))
