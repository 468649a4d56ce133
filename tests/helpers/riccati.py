"""The QP data a test captured at a Riccati solve, as matrices, and its reference solution
(no tests here; used by ``test_active_set_lq.py`` and ``test_p2_riccati.py``)."""

from __future__ import annotations

import scipy.sparse as sp

import solvers
from solvers.base import QPResult


def workspace_matrices(ws, data: dict) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """``(P, A)`` (``P``: its upper triangle) of the workspace ``ws``'s patterns with the
    captured values ``data["P"]``, ``data["A"]``."""
    P = sp.csc_matrix((data["P"], ws.P_pattern.indices, ws.P_pattern.indptr), shape=ws.P_pattern.shape)
    A = sp.csc_matrix((data["A"], ws.A_pattern.indices, ws.A_pattern.indptr), shape=ws.A_pattern.shape)
    return P, A


def tight_solution(ws, data: dict) -> QPResult:
    """The captured QP solved by Clarabel at tolerances of 1e-10, checked solved."""
    P_up, A = workspace_matrices(ws, data)
    ref = solvers.get("clarabel", eps_abs=1e-10, eps_rel=1e-10)
    ref.setup(P_up, data["q"], A, data["l"], data["u"])
    res = ref.solve()
    assert res.status is solvers.QPStatus.SOLVED
    return res
